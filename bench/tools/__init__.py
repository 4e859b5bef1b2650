"""The command-line tools: `face-filter analyze`'s memory, batch annotate's throughput."""
