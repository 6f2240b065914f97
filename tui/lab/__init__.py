"""The lab study in the terminal: the locked-frame app, its questionnaire screen and their widgets."""
