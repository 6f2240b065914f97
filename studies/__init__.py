"""Study files: a stimulus set described as data (see core.stimuli.study.design)."""
