"""Demonstration stores: schema, resumable atomic writer, reader and window sampler."""
