"""vcontroller: a virtual MTS FlexTest/793-style controller for rehearsing hybrid tests."""

__version__ = "0.1.0"
