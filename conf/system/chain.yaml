# A chain of masses (pipeline/systems/chain.py):
#   ground --[k_1, c_1]-- m_1 --[k_2, c_2]-- m_2 -- ... -- m_n --[end_stiffness, end_damping]-- ground
# Element i (a spring and a damper) joins mass i to mass i-1, element 1 joins mass 1 to
# the ground. Lists hold one value per mass; change them together (system.masses=[1,1]
# system.stiffnesses=[1,1]). The chain of one mass is the SMD.
defaults:
  - chain_schema
  - _self_
masses: [1.0, 1.0, 1.0]        # m_1 .. m_n [kg], mass 1 next to the ground
stiffnesses: [1.0, 1.0, 1.0]   # element stiffnesses k_1 .. k_n [N/m]
zeta: 0.05                     # element damping ratio [-]: c_i = 2 zeta sqrt(k_i / m_i) m_i
dampings: null                 # or the element dampings c_1 .. c_n [N s/m] (with zeta=null)
end_stiffness: 0.0             # last mass to the ground [N/m]; 0: a free end
end_damping: 0.0               # last mass to the ground [N s/m]
actuators: [1]                 # masses (1-based) driven by a control force, one input each
