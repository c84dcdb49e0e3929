"""Link schemes served from outside the ground-station core (entry points in pyproject.toml):
`sim://`, the emulated firmware in this process. `replay:` lives in the core's link package
but is a plug-in of the same kind."""
