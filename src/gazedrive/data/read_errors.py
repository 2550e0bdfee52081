"""What a damaged npz or parquet file raises, and the one-line reason the readers give for it."""

from __future__ import annotations

import struct
import zipfile
import zlib

import pyarrow as pa

# What a damaged npz / parquet raises inside numpy, zipfile, zlib and pyarrow.
NPZ_ERRORS = (
    zipfile.BadZipFile,
    zlib.error,
    OSError,
    ValueError,
    KeyError,
    EOFError,
    struct.error,
    NotImplementedError,
    MemoryError,
    OverflowError,
    TypeError,
)
PARQUET_ERRORS = (pa.ArrowException, OSError, ValueError, MemoryError, OverflowError)
# ... and what decoding a parquet's JSON metadata adds: json's decode errors are ValueErrors,
# a deeply nested document a RecursionError.
PARQUET_JSON_ERRORS = (*PARQUET_ERRORS, RecursionError)
# ... and what Table.to_pandas raises on damaged "pandas" schema metadata.
TO_PANDAS_ERRORS = (
    *PARQUET_ERRORS,
    KeyError,
    TypeError,
    IndexError,
    AttributeError,
    NotImplementedError,
)


def reason(exc: BaseException) -> str:
    """The first line of an exception's message (a one-line error names one cause)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
