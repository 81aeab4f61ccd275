"""Finding the pairs and lone shots in a user's folders, and naming them."""
