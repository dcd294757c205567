"""The problem of §II-§III-C and the simulation values of §IV: the environment (1)/(53), the reference
generator (46), the augmented regulation problem (47)-(49), the named scenarios, and a seeded family of
tasks drawn around them (:mod:`toolkit.model.tasks`)."""
