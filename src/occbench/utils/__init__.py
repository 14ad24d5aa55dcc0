"""Small helpers shared by the entry points: atomic files, config hashing."""

from occbench.utils.config import config_hash, resolved_container
from occbench.utils.io import atomic_write_bytes, atomic_write_json, atomic_write_text, read_json

__all__ = ["atomic_write_bytes", "atomic_write_json", "atomic_write_text", "config_hash", "read_json",
           "resolved_container"]
