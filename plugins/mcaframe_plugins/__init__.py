"""The bundled mcaframe plugins: the seed paper's laws and their alternatives.

They are registered through the ``mcaframe`` entry-point group in ``pyproject.toml``, exactly
as a third-party plugin package would be.
"""
