"""The benchmark verbs, one module per job, each importing what it times: speed targets are judged by the
figures these print (JSON), never by timed tests (docs/benchmarks.md)."""
