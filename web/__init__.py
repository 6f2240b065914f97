"""The study server: an ASGI app (FastAPI) over :mod:`core.study`, with plain HTML+JS pages."""
