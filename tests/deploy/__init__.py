"""Tests of the numpy-only deploy path (jaxiil/deploy)."""
