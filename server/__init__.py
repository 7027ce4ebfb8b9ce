"""exoconsole server: the command line now; the FastAPI app, storage and viewer come next.

Depends on :mod:`exocore`, never the other way round.
"""
