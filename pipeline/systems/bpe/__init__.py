"""The beam-piezoelectrics-electronics (BPE) system of thesis section 3.2: beam, piezo
patches, the charge-amplifier circuit and what a BPE run adds (op-amp models, ratings,
root locus, Bode)."""
