"""The ground-station daemon (`flotilla run`): fleet state, allocator and their I/O around them."""
