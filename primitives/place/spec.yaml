# Safe placing (paper, section 4): <place, body(F), body(A)>.
name: place
description: Place the function object's part in the anchor's part, the body-to-body placement of safe placing.
signature: [function, anchor]
model:
  config: small
