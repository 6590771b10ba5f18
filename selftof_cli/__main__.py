"""Allow `python -m selftof_cli`."""

from selftof_cli.main import main

main()
