"""One profile per registered env id, and the env ids, episodes and computer players."""
