# How a fitted left leg of this folder becomes the right one (read by `flycompile run fit` for its
# mirrored spec): the paper mirrored its fitted left foreleg to the right (Özdil, Ning et al. 2025).
# The plane is the thorax's sagittal plane in the ground frame of these specs; rename is [from, to]
# substring rules, as the spec language's mirror.rename.
plane: xy
rename: [[LF, RF]]
description: "The fitted left foreleg mirrored to the right (reflection through the ground xy plane, the thorax's sagittal plane)."
header: "the fitted left foreleg mirrored to the right."
