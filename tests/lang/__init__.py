"""Tests of the .cpm language, the primitive registry and their commands (cpmlang.lang)."""
