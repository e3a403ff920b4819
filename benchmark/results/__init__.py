"""Results: records (one JSON file per cell), statistics, score tables and plots."""
