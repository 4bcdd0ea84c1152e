"""sloshgen: the Kibzun & Miroshkin (2009) spacecraft-with-slosh model, derived, verified, generated."""

__version__ = "0.1.0"
