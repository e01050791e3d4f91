"""Policies over cached token sets: the BAKU-style transformer, its normalisation and runner."""
