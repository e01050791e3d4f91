"""Feature stores: frozen-encoder tokens per camera and step, one store per (suite, encoder)."""
