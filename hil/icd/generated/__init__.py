"""Code generated from the ICD sources; do not edit (see hil/icd/build_dialect.py)."""
