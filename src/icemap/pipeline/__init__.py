"""Mission analysis: chunked, resumable runs of the core over a whole video, then the tables."""
