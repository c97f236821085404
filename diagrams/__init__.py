"""Diagram builders of lflh-drake (installed as ``lflh_drake.diagrams``)."""
