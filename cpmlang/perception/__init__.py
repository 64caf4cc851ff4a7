"""Perception: the learned part segmenter g_phi and the raw-scene pipeline (plane, objects, parts)."""
