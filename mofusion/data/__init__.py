"""Data: motion sources, the prepared-corpus cache, typed batches and the data module."""
