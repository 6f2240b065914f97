"""Stimuli: recordings turned into study material.

Takes recordings; gives re-narrations in other frames, plan-view and front-view
videos per task with subtitles and manifests, and the audit of every line.
"""
