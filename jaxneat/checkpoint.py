"""Checkpoints of the whole evolution state as one ``.npz`` file: arrays as arrays, everything else (config,
generation, species counters, random generator state, history) as a JSON string inside it. No pickle: the
file loads with ``np.load(allow_pickle=False)``. Writes are atomic (temporary file, fsync, rename), so an
interrupted save never leaves a broken checkpoint behind.

Resuming is exact: a run of 2N generations equals N generations, a checkpoint, a load and N more.
"""

from __future__ import annotations

import json

import numpy as np

from jaxneat.config import NEATConfig
from jaxneat.genome import FIELD_DTYPES, Genome, Population
from jaxneat.genome_io import save_npz
from jaxneat.innovation import InnovationRecord
from jaxneat.state import NEATState
from jaxneat.species import SpeciesSet

FORMAT = "jaxneat-checkpoint"
VERSION = 1


def save_checkpoint(path, state: NEATState) -> None:
    """Save ``state`` to ``path`` (an .npz file), atomically."""
    arrays = {f"population/{k}": v for k, v in state.population.arrays().items()}
    arrays.update({f"representatives/{k}": v for k, v in state.species.representatives.arrays().items()})
    arrays["member_species"] = state.member_species
    for name in ("ids", "created", "last_improved", "best_fitness"):
        arrays[f"species/{name}"] = getattr(state.species, name)
    arrays.update({f"innovation/{k}": v for k, v in state.innovation.to_arrays().items()})
    best = state.best_genome
    if best is not None:
        arrays.update({f"best/{name}": getattr(best, name) for name in FIELD_DTYPES
                       if name not in ("node_valid", "conn_valid")})
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "config": state.config.to_dict(),
        "generation": state.generation,
        "compatibility_threshold": state.compatibility_threshold,
        "next_species_id": state.species.next_id,
        "rng_state": state.rng_state,
        "best_fitness": None if best is None else best.fitness,
        "history": list(state.history),
    }
    arrays["meta"] = np.array(json.dumps(meta))
    save_npz(path, **arrays)


def load_checkpoint(path) -> NEATState:
    """Load a state saved by ``save_checkpoint`` (never unpickles anything)."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise ValueError(f"{path}: not a {FORMAT} version {VERSION} file "
                         f"(format {meta.get('format')!r}, version {meta.get('version')!r})")

    def population(prefix):
        return Population(**{name: arrays[f"{prefix}/{name}"].astype(FIELD_DTYPES[name]) for name in FIELD_DTYPES})

    species = SpeciesSet(
        ids=arrays["species/ids"], created=arrays["species/created"],
        last_improved=arrays["species/last_improved"], best_fitness=arrays["species/best_fitness"],
        representatives=population("representatives"), next_id=int(meta["next_species_id"]))
    innovation = InnovationRecord.from_arrays(
        {name.split("/", 1)[1]: value for name, value in arrays.items() if name.startswith("innovation/")})
    best = None
    if meta["best_fitness"] is not None:
        best = Genome(**{name: arrays[f"best/{name}"] for name in FIELD_DTYPES
                         if name not in ("node_valid", "conn_valid")}, fitness=meta["best_fitness"])
    return NEATState(
        config=NEATConfig.from_dict(meta["config"]),
        generation=int(meta["generation"]),
        population=population("population"),
        member_species=arrays["member_species"],
        species=species,
        innovation=innovation,
        compatibility_threshold=float(meta["compatibility_threshold"]),
        rng_state=meta["rng_state"],
        best_genome=best,
        history=tuple(meta["history"]),
    )

