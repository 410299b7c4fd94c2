"""Layer 0, core: errors, atomic file I/O, tables (CSV), fit-record files, the process pool. Imports nothing above it."""
