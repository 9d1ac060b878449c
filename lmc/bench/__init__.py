"""The benchmark harness: in-process trials over the lockstep sim (:mod:`.trials`), convergence from many
starts (:mod:`.convergence`) and search (:mod:`.search`)."""
