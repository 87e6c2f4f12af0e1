"""The applications on top of the library: the ``fbsfast`` command line
(:mod:`.cli`), batch jobs (:mod:`.jobs`: ``fbsfast couple`` / ``fbsfast
tpa`` with dask), the demos (:mod:`.demo`, :mod:`.demo_tpa`) and the
interactive 3-D view (:mod:`.view3d`). Nothing below imports from here."""
