"""One module per command: the replay engine, record, inspect (view / filter), demo, plots, the reference robot."""
