"""exocore: models, routines, controllers and the simulator of the exoconsole control core.

Layering: exocore imports no web, database or viewer code, and its maths (models, routines,
controllers, simulator, metrics) reads no clock, environment or files; time and configuration
are passed in.
"""

__all__: list[str] = []
