"""The toolkit's version (in a module of its own: the package root and the files it writes read
it without importing each other)."""

__version__ = "0.1.0"
