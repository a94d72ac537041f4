"""Outputs: files written atomically, plots, the study's files and the reproduction report.

- `files`: atomic writers (CSV that reads back bit for bit, JSON, text);
- `plots`: plot helpers, each taking an ``ax`` and returning it;
- `simulation`: ``simulate.csv`` and ``simulate.png`` of a closed-loop run;
- `page`: ``report.html``, the study as one self-contained page (plotly embedded);
- `reproduction`: `write_study` (the study's files) and `write_reproduction`
  (docs/reproduction.md).

May import everything below it; nothing imports it but the CLI and the notebooks.
"""
