"""The cache of node outputs: entries, their artifacts, atomic writes."""
