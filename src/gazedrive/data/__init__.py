"""On-disk episode datasets: writer, reader and torch datasets."""
