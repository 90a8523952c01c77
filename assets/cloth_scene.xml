<!-- clothlift scene template: a flexcomp grid cloth on a table, two mocap grippers, a top-down camera.
     Placeholders are filled from cloth_env.sim.config.SceneConfig by cloth_env.sim.scene.build_scene_xml. -->
<mujoco model="clothlift">
  <compiler autolimits="true"/>
  <option timestep="${timestep}" solver="Newton" iterations="${iterations}" noslip_iterations="${noslip}" tolerance="1e-8"
          integrator="${integrator}" cone="pyramidal" gravity="0 0 -9.81"/>
  <size memory="${memory}"/>
  <visual>
    <map znear="${znear_rel}" zfar="${zfar_rel}"/>
    <global offwidth="${offwidth}" offheight="${offheight}" fovy="${fovy}"/>
    <quality shadowsize="0"/>
  </visual>
  <statistic extent="1.0" center="0 0 0"/>
  <asset>
    <texture name="wood" type="2d" builtin="checker" rgb1="0.55 0.45 0.35" rgb2="0.5 0.4 0.3" width="256" height="256"/>
    <material name="table" texture="wood" texrepeat="6 6"/>
    <material name="cloth" rgba="0.2 0.45 0.8 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 2.5" dir="0 0 -1" diffuse="0.8 0.8 0.8" specular="0.1 0.1 0.1"/>
    <light pos="1 1 2" dir="-0.5 -0.5 -1" diffuse="0.3 0.3 0.3"/>
    <geom name="table" type="plane" size="${table_half} ${table_half} 0.02" pos="0 0 0" material="table"
          friction="${table_friction} 0.005 0.0001"${table_contact}/>
    <camera name="depth" pos="${cam_pos}" xyaxes="1 0 0 0 1 0" fovy="${fovy}"/>
    <body name="gripper0" mocap="true" pos="0 0 ${park_z}">
      <geom type="sphere" size="0.012" rgba="0.9 0.2 0.2 1" contype="0" conaffinity="0"/>
    </body>
    <body name="gripper1" mocap="true" pos="0 0 ${park_z}">
      <geom type="sphere" size="0.012" rgba="0.2 0.8 0.2 1" contype="0" conaffinity="0"/>
    </body>
    <flexcomp name="cloth" type="grid" dim="2" count="${n} ${n} 1" spacing="${spacing} ${spacing} ${spacing}"
              pos="0 0 ${radius}" mass="${mass}" radius="${radius}" material="cloth">${elasticity}
      <edge equality="${edge_equality}" solref="${edge_solref}" solimp="${edge_solimp}"/>
      <contact selfcollide="${selfcollide}" condim="3" friction="${friction} 0.005 0.0001"
               solref="${contact_solref}" solimp="${contact_solimp}" margin="0.001"/>
    </flexcomp>
  </worldbody>
  <equality>
${grasp_equalities}
  </equality>
</mujoco>
