"""Study: participants rate a built stimulus set; their answers are kept in a database.

Takes a stimulus set (videos, subtitles, counterbalanced lists and the study file) and the
measures in ``instruments/``; gives counterbalanced assignment, the participant's path as a
state machine over a SQLAlchemy database with an append-only event log, simulated
participants (bots) that walk that path over HTTP, and a tidy export with a codebook.
The web server (``web/``) is a thin layer over these modules.
"""
