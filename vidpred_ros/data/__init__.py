"""Data: robot vector layout, preprocessing, bag reading, shards."""
