# Pouring (paper, section 3.1): <facing-up, handle(F), body(A)>.
name: facing_up
description: Keep the function object's part facing up, as a mug's handle when pouring (it avoids the anchor's body).
signature: [function, anchor]
model:
  config: small
