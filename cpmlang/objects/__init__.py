"""Procedural part-labelled object categories (see :mod:`cpmlang.objects.catalog`)."""

from cpmlang.objects.base import PartLabelledObject
from cpmlang.objects.catalog import CATEGORIES, PART_NAMES, TASKS

__all__ = ["CATEGORIES", "PART_NAMES", "TASKS", "PartLabelledObject"]
