"""The `selftof` command line: thin click commands over the selftof library."""
