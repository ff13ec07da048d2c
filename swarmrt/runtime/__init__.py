"""Process-per-robot runtime over Zenoh."""
