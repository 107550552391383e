"""Command-line interface (``otrbm``)."""
