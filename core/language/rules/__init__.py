"""The rules: a command interpreter grounded in the world's data and a phrasing narrator, no model."""
