# A pendulum on a driven cart (te.models.CartPole; docs/basis.md's cart-pole): theta passive (the
# rod's angle from the downward vertical), x active (the cart); friction c theta_dot on the hinge.
defaults:
  - cart_pole_schema
  - _self_

M: 1.0
m: 0.5
l: 1.0
g: 9.81
c: 0.0
