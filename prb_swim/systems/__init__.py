"""Layer 3, systems: the bistable spine (003), the flagellum propeller and its rigs (000/001), the microswimmer (002)."""
