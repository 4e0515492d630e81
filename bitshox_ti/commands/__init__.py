"""The `bitshox` command and its subcommands: cli, sweep, drive, bench."""
