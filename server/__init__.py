"""exoconsole server: the command line now; the FastAPI app, storage and viewer come next.

Depends on :mod:`exocore`, never the other way round. Importing it changes nothing in the
process (the loop and sweep processes get one BLAS thread where they are spawned, see
:mod:`exocore.spawn`).
"""
