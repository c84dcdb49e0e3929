"""Modal screens: confirmations, prompts, choices, parameters and help."""
