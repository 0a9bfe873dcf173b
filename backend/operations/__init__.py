"""Live operations: the service clock, the operations loop (a plan every control step from the
newest observations and forecast), the settings in force with their expiry and fallback,
applied settings and overrides. See docs/operations.md."""
