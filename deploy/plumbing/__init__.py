"""Command plumbing (torch-free): the command shape and exit codes, configs, atomic files, run locks, workers."""
