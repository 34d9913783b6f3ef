"""Every user file format, read and write: one TOML reader, one atomic writer, errors naming file and field."""
from mechhw.files.assembly import *  # noqa: F401,F403  (transitional: modules import from their own format module)
from mechhw.files.assembly import load_assembly  # noqa: F401
