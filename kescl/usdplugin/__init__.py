"""kescl's USD plugin folder: plugInfo.json (a resource plugin named "kescl") and the Sdr
shader definition kescl_fabric.usda (formats/usd-material.md, "The kescl shader")."""
