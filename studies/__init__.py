"""Study settings as data (TOML): lab.toml, what the lab participant's screen shows (docs/lab-and-report.md)."""
