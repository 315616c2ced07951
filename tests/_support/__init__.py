"""Helpers shared by test modules (imported as ``tests._support``; no test lives here)."""
