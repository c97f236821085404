"""Drake LeafSystems of lflh-drake (installed as ``lflh_drake.systems``)."""
