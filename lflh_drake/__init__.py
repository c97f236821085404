"""lflh-drake: Learning from Learned Hallucination on Drake."""

__version__ = "0.1.0"
