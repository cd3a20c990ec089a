"""The exit status of every ``servo-cosim`` command (``docs/cli.md#exit-status``).

0 success; 1 a simulation, an identification or a build failed; 2 a user
error (bad arguments or scenario file, or a value an FMU rejects before the
first step); 130 interrupted (Ctrl-C: the partial results are written and
marked incomplete); 143 terminated (SIGTERM, handled as Ctrl-C is).
"""
__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED", "EXIT_TERMINATED"]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

EXIT_TERMINATED = 143  # 128 + SIGTERM, what a shell reports for a process that SIGTERM ended
