"""Files in and out: atomic writes and checked output paths, TOML reading and writing, column (CSV) files,
the thesis's three track files and the provenance sidecars.

Everything here is about bytes on disk and knows nothing of vehicles, tracks as geometry, or simulation: it may
import only :mod:`auscultador.errors` (and :mod:`auscultador.resources`). Every layer above may import it.

- :mod:`.outputs`: atomic writes, output-path checks, termination handling of partial files;
- :mod:`.tomlfile` / :mod:`.tomlwrite`: TOML reading with located errors, and a small TOML writer;
- :mod:`.columnfiles`: CSV column files (read, write, header);
- :mod:`.track_files`: ``trackInput.txt``, ``trackIrr.txt``, ``velProfile.txt`` (thesis formats);
- :mod:`.sidecar`: the JSON provenance sidecar written beside each output file.
"""
