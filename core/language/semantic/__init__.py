"""The semantic layer: indirect requests grounded by meaning, with two packaged models (wordllama's static
word embeddings and the all-MiniLM-L6-v2 sentence encoder run in numpy), and a short dialogue."""
