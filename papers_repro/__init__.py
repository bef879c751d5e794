"""Paper reproductions and studies: one subpackage per id, found by ``neuroadapt reproduce <id>``.

``papers_repro/<id>/`` holds everything about one paper (or study): its code (``__init__.py`` exposing
``run(quick: bool, out_dir: str | None, progress: bool) -> list[Claim]``, the experiments, the
paper-only blocks), its configs, its script ``run.py`` and ``REPORT.md``.  A new folder with such
an ``__init__.py`` is a new reproduction: :mod:`neuroadapt.repro` lists the subpackages of this
package, so nothing is registered and nothing reinstalled.  The library never imports a paper
except to run it.
"""
