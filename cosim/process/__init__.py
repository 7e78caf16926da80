"""Process plumbing: temporary directories owned by a process, atomic files, SIGINT/SIGTERM, the exit guard against the pythonfmu binary."""
