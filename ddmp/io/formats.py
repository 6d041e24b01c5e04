"""The registry of mesh file formats: suffix -> the module ``ddmp.io.<module>`` with its reader
``read_<module>`` and writer ``write_<module>``. A new format is one module and one line here.

Nothing but strings, so that the command line names the formats without loading torch.
"""
FORMATS = {".obj": "obj", ".off": "off", ".ply": "ply", ".stl": "stl"}


def names(sep: str = ", ") -> str:
    """The formats' names for messages and help texts: ``OBJ, OFF, PLY, STL``."""
    return sep.join(s[1:].upper() for s in FORMATS)


def suffixes(sep: str = "|") -> str:
    """``obj|off|ply|stl``."""
    return sep.join(s[1:] for s in FORMATS)
