"""The Taichi engine: one module per stage of a step.

kinds        -- IntEnums for body and static kinds
quaternion   -- unit-quaternion helpers
geometry     -- closest points between dilated primitives (narrow phase)
contact_law  -- Eqs. 1-3: spring-dashpot normal force, tangential spring with history
neighbours   -- grid broad phase, Verlet lists with skin
motion       -- central-difference translation, Walton-Braun rotation
solver       -- Simulation: fields, the step as a list of stages, read-back
"""
