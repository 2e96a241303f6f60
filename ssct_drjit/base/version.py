"""The package's version (rows and manifests record it, with the git commit where there is one)."""
__version__ = "0.1.0"
