"""Printable parts from a layered design (paper Sec. 6.4): solids, STL/3MF, motion.csv, SVG/DXF layers.

Needs the ``fab`` extra (manifold3d, trimesh, lxml for 3MF, ezdxf). The modules:
``solids`` (links, pins, caps, gears, walls from plain geometry), ``parts`` (an Assembly +
layers + print profile -> named parts), ``motion`` (placements over the cycle),
``export`` (the files), ``layers2d`` (laser-cut outlines), ``gears`` (gear solids).
"""
