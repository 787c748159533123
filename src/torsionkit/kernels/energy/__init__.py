"""Energy kernels: pair forms, bonded terms, cell lists, the pair cache, totals and changes."""

__all__: list[str] = []
