"""Every user file format, read and written here; errors name the file and the field.

One TOML reader (``toml.read_toml``), one atomic writer (``atomic.write_all``: all files
of a job or none). Formats: ``assembly`` (TOML), ``device`` (TOML), ``print_profile``
(TOML), ``profile`` (phase-profile CSV), ``target`` (target curve CSV / SVG), ``database``
(motion database NPZ), ``metric`` (metric and labelled-pairs JSON), ``series`` (marker
and torque CSV), ``mjcf`` (MuJoCo XML).
"""


def __getattr__(name):
    if name == "load_assembly":  # the most used reader, kept reachable as mechhw.files.load_assembly
        from mechhw.files.assembly import load_assembly

        return load_assembly
    raise AttributeError(f"module 'mechhw.files' has no attribute {name!r}")
