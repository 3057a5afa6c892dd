"""Drosophila melanogaster: the leg specs (YAML), their sources (``source/``, ``meshes/``), the species' data kept
beside the specs (``literature_roles.yaml``) and the generators that write the specs (:mod:`.generators`)."""
