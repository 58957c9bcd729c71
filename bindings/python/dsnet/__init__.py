"""libdsnet Python package: converters and exporters for libdsnet's file formats, and a ctypes
binding to the runtime library."""

__version__ = "0.1.0"
