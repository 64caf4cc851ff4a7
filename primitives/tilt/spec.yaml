# Pouring (paper, section 3.1): <tilt, body(F), body(A)>.
name: tilt
description: Tilt the function object's part over the anchor's part, as the body of a vessel that pours.
signature: [function, anchor]
model:
  config: small
