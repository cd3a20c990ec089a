"""The native FMUs: the same three blocks as the pythonfmu slaves, in C, needing no Python.

Each model's C core reads and writes its variables through a struct generated from the
declarations the pythonfmu slave registers (:func:`variables_header`), so a variable
cannot exist on one side only.
"""

#: The native FMUs' folder inside the FMU folder (``dist/native/``).
NATIVE_FOLDER = "native"
