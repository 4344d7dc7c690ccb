"""Datasets: on-disk formats, loaders and readers of public annotation formats."""
