"""Files in and out: the table reader, the output folder writer, rerun recordings."""
