"""Study files as data: stimulus sets described as data (see core.stimuli.study.design), and lab.toml, what
the lab participant's screen shows (docs/lab-and-report.md)."""
