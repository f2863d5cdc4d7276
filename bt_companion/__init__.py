"""bt_companion: a group-companion robot as a py_trees behaviour tree."""

__version__ = "0.1.0"
