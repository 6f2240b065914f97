"""The model layers: a language model as command interpreter and narrator, constrained and guarded."""
