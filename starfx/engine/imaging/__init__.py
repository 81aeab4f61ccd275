"""Reading and writing images: OpenImageIO, PNG, HEIF, RAW, a user's files."""
