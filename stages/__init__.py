"""The bundled rally stages (TOML files and their heightmaps), installed as ``bitshox_ti.stages``;
see :mod:`bitshox_ti.world.stage`."""
