"""Built-in scenario files, shipped with the package (``corral list`` shows them)."""
