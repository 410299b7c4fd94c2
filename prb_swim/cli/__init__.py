"""Layer 5, cli: argument parsing, printing and exit codes; the only code that does them."""
