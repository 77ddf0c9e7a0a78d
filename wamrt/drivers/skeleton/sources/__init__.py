"""Skeleton source backends, one module each (see :mod:`wamrt.drivers.skeleton.source`)."""
