"""The ``fitkit`` command line (installed as the ``fitkit_cli`` package). Thin: parse, call, print."""
