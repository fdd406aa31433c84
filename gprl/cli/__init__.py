"""The ``gprl`` command line: argument parsing, sub-command handlers, run directories, reports, bench."""
