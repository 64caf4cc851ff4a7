# Pouring (paper, section 3.1): <align, rim(F), rim(A)>.
name: align
description: Align the two parts, as the rims of the vessels when pouring.
signature: [function, anchor]   # align(<part of F>, <part of A>)
model:
  config: small
