"""Read Prometheus exposition text with prometheus-client's own parser (which also checks it is valid)."""

from __future__ import annotations

from prometheus_client.parser import text_string_to_metric_families

__all__ = ["sample", "samples", "types"]


def samples(text: str) -> dict[tuple[str, frozenset[tuple[str, str]]], float]:
    """Every sample: ``(name, labels) -> value``."""
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            out[(s.name, frozenset(s.labels.items()))] = s.value
    return out


def sample(text: str, name: str, /, **labels: str) -> float | None:
    """The value of one sample, ``None`` if absent."""
    return samples(text).get((name, frozenset(labels.items())))


def types(text: str) -> dict[str, str]:
    """Family name -> type (``counter``, ``gauge``, ``histogram``...)."""
    return {fam.name: fam.type for fam in text_string_to_metric_families(text)}
