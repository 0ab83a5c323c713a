"""Run records: an append-only, crash-safe MCAP log of what the cell did, and its replay."""
