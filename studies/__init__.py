"""Studies built on the paper's reproduction: one folder each (``studies/<name>/``) with its script
(``python -m studies.<name>``), its results, its tests and a README (the question, the answer with
its numbers, the command, the machine). A study imports :mod:`studies.shared` and ``experiments``,
never another study.
"""
