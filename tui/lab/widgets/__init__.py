"""Widgets of the lab study: one per file."""
