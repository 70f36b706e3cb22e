"""quadsat server side: adapts sim_core to the command line, HTTP, storage, batches and the live view."""
