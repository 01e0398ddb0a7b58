"""Speed and memory benchmarks (``slass bench``; each module also runs as
``python -m benchmarks.<name>``). They print figures measured side by side in one run."""
