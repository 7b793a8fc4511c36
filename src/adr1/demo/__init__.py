"""``adr1 demo``: the whole AD-R1 pipeline on the built-in world, ending in an HTML report."""
