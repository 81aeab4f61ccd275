"""``starfx tune``: a local page over the cache where a pair's look is tuned by hand."""
