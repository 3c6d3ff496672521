"""The package version, in a leaf module every stage may import (the facade re-exports it)."""

__version__ = "0.1.0"
