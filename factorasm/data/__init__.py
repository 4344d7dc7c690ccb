"""Datasets: on-disk formats, loaders, readers of public annotation formats, and the synthetic
twins (``factorasm.twins``) that write the format."""
