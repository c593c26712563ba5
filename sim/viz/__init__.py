"""What a person watches: the episode figure, its video and its MCAP log."""
