# BEAM1.M's layout (reading note 2: the text says the actuator is nearest the clamp,
# the script puts the sensor there; the published numbers follow the script).
# Patch order is the model's: pair1 is piezo 1, pair2 piezo 2. Add more in a file of
# your own beside this one (system/patches=NAME); OmegaConf 2.3 refuses a new entry from
# the command line (+system.patches.pair3={...}: "dict is not a subclass of PatchConfig").
pair1:                 # actuator
  start: 0.03556       # [m] (1.4 in)
  end: 0.23876         # [m] (9.4 in)
  thickness: 0.000508  # [m] (0.02 in, each of the two patches)
  width: 0.0254        # [m]
  faces: pair
pair2:                 # sensor
  start: 0.00254       # [m] (0.1 in)
  end: 0.02794         # [m] (1.1 in)
  thickness: 0.000254  # [m] (0.01 in)
  width: 0.0254
  faces: pair
