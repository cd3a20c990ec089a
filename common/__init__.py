"""What the plant and the controller cores share (layer 0, standard library only).

Each FMU bundles this package next to its own core package (``build_fmus.py``), so
that a core and its FMU use one definition of:

* :mod:`servo_cosim.common.declarations`: a parameter field's metadata (unit, description,
  array size, allowed range) and the range check ``validate()`` applies;
* :mod:`servo_cosim.common.stribeck`: the Stribeck level g(v) and its slope;
* :mod:`servo_cosim.common.state`: a core's saved state as named fields in a versioned layout.

The cores import it as ``from common.<module> import ...``; inside an FMU the build
rewrites those imports to relative ones (``fmu_src/namespace.py``).
"""
