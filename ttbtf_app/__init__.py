"""ttbtf's faces over ttcore: the command line (no Qt) and the desktop application."""
