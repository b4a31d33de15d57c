"""`etts report`: metrics, paired comparisons, diagnostics, tables, plots and the report pages, read from a store.

`page.write_report` writes the Markdown and HTML pages; `metrics` the per-arm summaries that
`etts run` also prints. Everything here reads a store through `etts.eval.store.read_run`.
"""
