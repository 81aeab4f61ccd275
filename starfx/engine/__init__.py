"""The engine: graph, cache, runner and image IO; the only code that touches disk."""
