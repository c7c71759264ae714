"""Imported once by the planning pool's fork server, so every worker it forks starts with
the allocators (and what they import: numpy, scipy, torch) already in memory."""

from missions.allocators import allocator_names

ALLOCATORS = allocator_names()
