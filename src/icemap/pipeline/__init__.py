"""Mission analysis: chunked, resumable execution of the core over a whole video, then the tables."""
