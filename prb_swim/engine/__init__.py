"""Layer 1, engine: spec -> MJCF model -> one stepping loop -> trajectory -> metrics; hydrodynamics and actuators."""
