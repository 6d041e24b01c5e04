"""Mesh files in, mesh files out, and what happens to a mesh between the file and the fit.

* :mod:`ddmp.io.meshfile`: :func:`load`, :func:`save`, and :data:`READERS` / :data:`WRITERS`, made
  from the registry :data:`ddmp.io.formats.FORMATS` (one module per format, on the shared token
  table of :mod:`~ddmp.io.parsing`);
* :mod:`ddmp.io.cleanup`: validation, welding, ``--repair``, the map back to the input's vertices;
* :mod:`ddmp.io.files`: atomic writes (nothing half-written), CSV and markdown tables;
* :mod:`ddmp.io.data`: where the paper's meshes are looked up.
"""
