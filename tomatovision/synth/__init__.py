"""Procedural RGB-D greenhouse generator (scene -> ray casting -> labels -> dataset)."""
