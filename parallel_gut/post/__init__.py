"""Post-processing: the analysis of series, report and results pages, scaling studies, per-zone results,
the one plotting set-up."""
