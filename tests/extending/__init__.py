"""Code a researcher would keep outside ``src/`` (docs/extending.md): found on ``PYTHONPATH``."""
