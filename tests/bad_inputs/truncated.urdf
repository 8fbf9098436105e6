<robot name="cut">
  <link name="base"/>
  <link name="a"><inertial><mass value="1"/>
