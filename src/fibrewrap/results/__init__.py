"""Results: CSV, JSON and VTK writers, figures, the HTML report and the crash-safe store."""
