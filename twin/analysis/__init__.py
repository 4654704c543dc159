"""Linear models of the rig and what engineers read off them: plant, closed loop, unbalance response, Campbell."""
