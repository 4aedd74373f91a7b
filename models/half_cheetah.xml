<!--
  HalfCheetah for batchrl's HalfCheetah-v1. Written for this project; every
  physical parameter equals Gymnasium 1.4.0's half_cheetah.xml. That file reaches
  its masses through settotalmass="14", which MuJoCo 3.17 deprecates: here each
  body carries the mass, centre of mass and principal inertia that settotalmass
  produces (values read off the model MuJoCo 3.17.0 compiles from Gymnasium's file,
  bit for bit), so inertiafromgeom is "false". Visual-only elements are left out.
-->
<mujoco model="cheetah">
  <compiler angle="radian" inertiafromgeom="false"/>
  <default>
    <joint armature=".1" damping=".01" limited="true" solimplimit="0 .8 .03" solreflimit=".02 1" stiffness="8"/>
    <geom conaffinity="0" condim="3" contype="1" friction=".4 .1 .1" rgba="0.8 0.6 .4 1" solimp="0.0 0.8 0.01" solref="0.02 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1"/>
  </default>
  <option gravity="0 0 -9.81" timestep="0.01"/>
  <worldbody>
    <geom conaffinity="1" condim="3" name="floor" pos="0 0 0" rgba="0.8 0.9 0.8 1" size="40 40 40" type="plane"/>
    <body name="torso" pos="0 0 .7">
      <inertial pos="0.15238987816307403 0.0 0.025398313027179008" quat="0.5224297915933479 0.4765155956059912 0.4765155956059912 0.5224297915933479" mass="6.25020920502092" diaginertia="0.8971176881117434 0.8856554522351578 0.01796092340796636"/>
      <joint armature="0" axis="1 0 0" damping="0" limited="false" name="rootx" pos="0 0 0" stiffness="0" type="slide"/>
      <joint armature="0" axis="0 0 1" damping="0" limited="false" name="rootz" pos="0 0 0" stiffness="0" type="slide"/>
      <joint armature="0" axis="0 1 0" damping="0" limited="false" name="rooty" pos="0 0 0" stiffness="0" type="hinge"/>
      <geom fromto="-.5 0 0 .5 0 0" name="torso" size="0.046" type="capsule"/>
      <geom axisangle="0 1 0 .87" name="head" pos=".6 0 .1" size="0.046 .15" type="capsule"/>
      <body name="bthigh" pos="-.5 0 0">
        <inertial pos="0.1 0.0 -0.13" quat="-0.32328956686350335 -0.0 -0.9463000876874145 -0.0" mass="1.5435146443514645" diaginertia="0.01684433958158996 0.01684433958158996 0.0015760215899581589"/>
        <joint axis="0 1 0" damping="6" name="bthigh" pos="0 0 0" range="-.52 1.05" stiffness="240" type="hinge"/>
        <geom axisangle="0 1 0 -3.8" name="bthigh" pos=".1 0 -.13" size="0.046 .145" type="capsule"/>
        <body name="bshin" pos=".16 0 -.25">
          <inertial pos="-0.14 0.0 -0.07" quat="0.5276199315484069 -0.0 -0.8494805517684643 -0.0" mass="1.5874476987447697" diaginertia="0.018267419079497905 0.018267419079497905 0.0016225027615062756"/>
          <joint axis="0 1 0" damping="4.5" name="bshin" pos="0 0 0" range="-.785 .785" stiffness="180" type="hinge"/>
          <geom axisangle="0 1 0 -2.03" name="bshin" pos="-.14 0 -.07" rgba="0.9 0.6 0.6 1" size="0.046 .15" type="capsule"/>
          <body name="bfoot" pos="-.28 0 -.14">
            <inertial pos="0.03 0.0 -0.097" quat="0.9909013312045479 -0.0 -0.1345903110073483 -0.0" mass="1.0953974895397491" diaginertia="0.0063524232635983275 0.0063524232635983275 0.0011019136401673642"/>
            <joint axis="0 1 0" damping="3" name="bfoot" pos="0 0 0" range="-.4 .785" stiffness="120" type="hinge"/>
            <geom axisangle="0 1 0 -.27" name="bfoot" pos=".03 0 -.097" rgba="0.9 0.6 0.6 1" size="0.046 .094" type="capsule"/>
          </body>
        </body>
      </body>
      <body name="fthigh" pos=".5 0 0">
        <inertial pos="-0.07 0.0 -0.12" quat="0.9663899781345132 0.0 0.2570805518921551 0.0" mass="1.4380753138075317" diaginertia="0.013739643347280341 0.013739643347280341 0.0014644667782426782"/>
        <joint axis="0 1 0" damping="4.5" name="fthigh" pos="0 0 0" range="-1 .7" stiffness="180" type="hinge"/>
        <geom axisangle="0 1 0 .52" name="fthigh" pos="-.07 0 -.12" size="0.046 .133" type="capsule"/>
        <body name="fshin" pos="-.14 0 -.24">
          <inertial pos="0.065 0.0 -0.09" quat="0.955336489125606 -0.0 -0.29552020666133955 -0.0" mass="1.200836820083682" diaginertia="0.008222108619246861 0.008222108619246861 0.001213468451882845"/>
          <joint axis="0 1 0" damping="3" name="fshin" pos="0 0 0" range="-1.2 .87" stiffness="120" type="hinge"/>
          <geom axisangle="0 1 0 -.6" name="fshin" pos=".065 0 -.09" rgba="0.9 0.6 0.6 1" size="0.046 .106" type="capsule"/>
          <body name="ffoot" pos=".13 0 -.18">
            <inertial pos="0.045 0.0 -0.07" quat="0.955336489125606 -0.0 -0.29552020666133955 -0.0" mass="0.8845188284518829" diaginertia="0.003529109456066946 0.003529109456066946 0.0008788040167364017"/>
            <joint axis="0 1 0" damping="1.5" name="ffoot" pos="0 0 0" range="-.5 .5" stiffness="60" type="hinge"/>
            <geom axisangle="0 1 0 -.6" name="ffoot" pos=".045 0 -.07" rgba="0.9 0.6 0.6 1" size="0.046 .07" type="capsule"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor gear="120" joint="bthigh" name="bthigh"/>
    <motor gear="90" joint="bshin" name="bshin"/>
    <motor gear="60" joint="bfoot" name="bfoot"/>
    <motor gear="120" joint="fthigh" name="fthigh"/>
    <motor gear="60" joint="fshin" name="fshin"/>
    <motor gear="30" joint="ffoot" name="ffoot"/>
  </actuator>
</mujoco>
