"""The checks of untrusted input that run before anything is built, and before JAX is loaded.

A command refuses a bad model file, spec, symbol name or output target in a fraction of a second, with one
line naming the file and the field, because these modules import nothing but the standard library (and
``fitkit._atomic``): ``model_file`` (a model file's size, nesting, fields, lobe types and parameter ranges),
``spec_text`` (a spec's length, characters and number of terms), ``names`` (symbol prefixes valid in C, GLSL
and HLSL at once) and ``outputs`` (export targets, output folders and report folders). The library's loaders
and writers run the same checks; the command line runs them first (tests/test_doors.py proves it imports no
JAX for a refused input).
"""
