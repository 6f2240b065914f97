"""The rules: a command interpreter grounded in the world's data and a phrasing narrator, no model.

``text`` normalises and checks the user's words, ``clauses`` reads them with the
cue lists, ``grounding`` scores the world's waypoints against them, and
``interpreter`` (RulesInterpreter) decides; ``narrator`` (RulesNarrator) says a
snapshot from the phrasings of ``prompts/phrasings.toml``.
"""
