"""Datasets: the on-disk format with its validating loaders and writers (``format/``), readers of
other formats (``readers/``), and sensing: ArUco markers and the marker-to-part fusion
(``sensing/``). The synthetic twins that write the format are a layer above, ``factorasm.twins``."""
