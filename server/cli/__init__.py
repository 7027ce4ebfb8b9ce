"""The ``exoconsole`` command line.

:mod:`server.cli.entry` is the console script (the process edge: environment defaults before
numpy loads), :mod:`server.cli.main` the parser (:func:`~server.cli.main.build_parser`) and the
simulation commands; ``serve``, ``sweep`` and ``reproduce`` have a module each, and
:mod:`server.cli.options` holds the argument parsing and output-file helpers they share.

Importing this package loads nothing else, so ``server.cli.entry`` can still set the BLAS
thread count before numpy is imported.
"""
