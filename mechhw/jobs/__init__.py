"""One module per command: files in -> files out. The CLI and the GUI both call these."""
