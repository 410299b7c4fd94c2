"""The bistable fiberglass spine (003)."""
