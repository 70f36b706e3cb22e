"""``quadsat`` subcommands, one module each."""
