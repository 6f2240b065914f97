"""The study measures as data (TOML): see default.toml and docs/study.md."""
