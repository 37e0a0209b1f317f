"""Column layout of the material table that the kernels read (one row per material).

The kernels take a plain float64 array ``mat (n_materials, N_PARAM)``; these integer constants name
its columns. Build the table with :func:`mca_fem.mca.model.material_table`.
"""

# elastic moduli [Pa], density [kg/m^3]
E = 0
NU = 1
RHO = 2
G = 3
LAM = 4  # 3D Lame lambda, used in 2D plane strain too
K = 5  # 3D bulk modulus lambda + 2G/3
# J2 plasticity: yield stress [Pa] (0 = elastic), hardening modulus H [Pa], 1.0 = kinematic
YIELD = 6
HARD = 7
KINEMATIC = 8
# fracture: criterion code (see CRIT_*), its two parameters [strain or Pa]
CRIT = 9
CRIT_A = 10
CRIT_B = 11
# Coulomb friction coefficient of unlinked pairs [-]
FRICTION = 12
# moment (bending + twist) stiffness per unit contact area: k_m = C_MOMENT * G * r [Pa m]
C_MOMENT = 13
# healing of unlinked pairs: pressure [Pa] (0 = off) sustained for a time [s]
HEAL_P = 14
HEAL_T = 15
# strain over which an unlinked contact's normal stiffness ramps from 0 to lam + 2G [-]
CONTACT_ONSET = 16
N_PARAM = 17

# fracture criterion codes (column CRIT)
CRIT_NONE = 0
CRIT_STRAIN = 1  # CRIT_A = critical equivalent pair strain eps_crit [-], total strain measure
CRIT_STRESS = 2  # CRIT_A = critical equivalent stress sigma_crit [Pa]
CRIT_DRUCKER_PRAGER = 3  # CRIT_A = tensile strength sigma_t, CRIT_B = compressive sigma_c [Pa]
CRIT_STRAIN_ELASTIC = 4  # as CRIT_STRAIN, the shear part from the elastic traction only

# pair (slot) states
FREE = 0  # empty slot
LINKED = 1  # one solid
CONTACT = 2  # unlinked: a crack face or another body; compression and friction only
BREAKING = 3  # transient: linked pair meeting its criterion, unlinked after the force pass
HEALING = 4  # transient: unlinked pair that has been pressed long enough, relinked after it

# boundary-condition kinds of an automaton group
BC_NONE = 0
BC_FIXED = 1  # v = 0, omega = 0
BC_VELOCITY = 2  # v = value * history(t), omega = 0
BC_FORCE = 3  # external force value * history(t) added [N] (2D: N per unit thickness)
BC_SPRING = 4  # elastic support to the initial position, stiffness value[0] [N/m]
BC_DASHPOT = 5  # viscous (absorbing) support, coefficient value[0] [N s/m]
