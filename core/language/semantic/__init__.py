"""The semantic layer: indirect requests grounded by a small static embedding model (wordllama)."""
