# Safe placing (paper, section 4): <contain, head(F), body(A)>.
name: contain
description: Contain the function object's part in the anchor's part, as a knife's head inside a holder, for safety.
signature: [function, anchor]
model:
  config: small
