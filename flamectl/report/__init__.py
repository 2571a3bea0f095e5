"""``flamectl report``: Tables I/II, figures, and the HTML/Markdown report of trials and fits.

- :mod:`flamectl.report.collect` — find trial folders, folders of trials, sessions with fits;
  damaged inputs are listed with a reason, never fatal.
- :mod:`flamectl.report.tables` — Table I re-computed from fits + images, Table II from results.
- :mod:`flamectl.report.figures` — the figures (matplotlib, Agg).
- :mod:`flamectl.report.html`, :mod:`flamectl.report.markdown` — the page and its twin.
- :mod:`flamectl.report.build` — puts it together and writes the output folder.

Import the submodules; this package imports nothing heavy on its own.
"""
