"""Floor 3, the environments: thin Gymnasium and PettingZoo adapters over the task core,
and matplotlib rendering."""
