"""The front door: the ``bpa`` command, the scan-to-mesh pipeline, the audit of a scan, the
paper's experiment, previews and benchmarks.

It stands on every floor below it (the Ball-Pivoting core ``bpa``, ``triangulation``,
``averaging`` and ``hardware``) and nothing below imports it. Import its modules directly
(``from bpa.app.pipeline import scan_to_mesh``); this package file imports nothing, so that
``bpa --help`` stays instant.
"""
