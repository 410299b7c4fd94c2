"""Layer 5, cli: argument parsing, printing and exit codes; the only code that does them.

``prb_swim.cli.main.main(argv)`` runs one ``prb-swim`` command (exit status 0, 2 bad input, 3
diverged); :mod:`~prb_swim.cli.common` declares the shared grammar; each command group (``model``,
``fit``, ``spine``, ``flagellum``, ``microswimmer``, ``sweep``, ``media``) has its own module with
``register(sub, parents)``.
"""
__all__ = ["main", "common", "model", "fit", "spine", "flagellum", "microswimmer", "sweep", "media"]
