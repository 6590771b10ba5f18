"""One module per subcommand; each exposes a click command named `command`.

The group discovers them here, so adding a command is adding a module. Modules import torch, rerun
and other heavy libraries inside their callbacks only, so `selftof --help` stays fast.
"""
