# recorder_node: every topic of the graph into one MCAP bag per run, rosbag2 layout.
recorder_node:
  ros__parameters:
    compression: zstd            # zstd | lz4 | none (per chunk)
    # topics / exclude (string arrays): record only / skip these; unset = every topic
    discovery_period_s: 0.1      # how often new topics are looked for, s
    # Crash safety: the open chunk is closed and fsynced this often, so a kill -9 loses at most
    # this much (plus one chunk's write). Smaller: safer, bigger file (each chunk compresses alone).
    flush_period_s: 0.5          # s
    chunk_size_kb: 1024          # a chunk is also closed when it reaches this size
    # Messages waiting for the writer thread; beyond this they are dropped and counted (never
    # blocking the DDS callbacks). 10000 is 80 s of the six 20 Hz control topics.
    queue_size: 10000
    # Split into <run>_0.mcap, <run>_1.mcap, ... (0 = one file <run>.mcap). `uwarm demo` reads
    # <run>.mcap, so leave these at 0 for demo runs; `uwarm report` takes the bag directory.
    # Memory: the MCAP writer keeps one chunk index per chunk until the file is closed, for the
    # file's summary: 0.94 KB each with the control topics, i.e. 6.8 MB per hour at a 0.5 s flush
    # (measured: tracemalloc over 7200 flushes, mcap 1.2; the 1-h soak's recorder grew 6.4 MB).
    # Splitting closes the file and frees it: the rig profile splits every 900 s.
    split_size_mb: 0.0           # MiB per file
    split_duration_s: 0.0        # s of log time per file
