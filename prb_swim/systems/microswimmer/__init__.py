"""The one-point-actuated microswimmer and its design study (002)."""
