<?xml version="1.0"?>
<package format="2">
  <name>moca_models</name>
  <version>0.1.0</version>
  <description>
    Models of MOCA (Franka Emika Panda on a Robotnik SUMMIT-XL STEEL with a Pisa/IIT SoftHand)
    and of the task scenes of Wu et al., RA-L 2019, for MOCA-Drake.
  </description>
  <maintainer email="moca-drake@users.noreply.github.com">MOCA-Drake</maintainer>
  <license>BSD-3-Clause</license>
</package>
