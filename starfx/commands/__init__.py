"""The commands of ``starfx``, one module each; ``starfx.cli`` imports one when it runs it."""
