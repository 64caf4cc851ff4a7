# Safe placing (paper, section 4): <touch, tip(F), bottom(A)>.
name: touch
description: Make the function object's part touch the anchor's part, as a tool's tip on the holder's bottom.
signature: [function, anchor]
model:
  config: small
