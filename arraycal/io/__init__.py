"""Readers and writers of the file contract (docs/formats.md): they build and write the domain
types of ``arraycal.data`` and ``arraycal.results`` and import no computation."""
