# An analytic relation (cpmlang/compose/analytic.py): no weights, an energy added as guidance.
name: level
kind: analytic
description: F tilts at most 10 degrees from its observed orientation (it may turn about the vertical), along the path by default; 'until U' ends the path at fraction U.
signature: [function]           # level(<part of F>), usually level(F)
energy: cpmlang.compose.energies:level
phases: [path, start, end, middle]    # the first is the default
