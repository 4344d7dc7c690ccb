"""Datasets: on-disk formats, loaders, readers of public annotation formats, and the synthetic
twins (``factorasm.data.synthetic``) that write the format."""
