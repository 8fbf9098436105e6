<robot name="axis">
  <link name="base"/><link name="a"/>
  <joint name="j" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
