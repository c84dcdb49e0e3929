"""The TUI's panels; each renders a Snapshot (or a plan) and never touches the link."""
