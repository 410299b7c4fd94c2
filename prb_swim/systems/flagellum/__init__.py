"""The soft flagellum propeller: the module, the merry-go-round rig, the four-flagella vehicle, drag-lift fits (000/001)."""
