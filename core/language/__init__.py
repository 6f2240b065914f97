"""Language layers: the command interpreter (words -> decision) and the narrator (state -> words)."""
