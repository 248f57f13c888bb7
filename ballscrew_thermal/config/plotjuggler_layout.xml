<?xml version='1.0' encoding='UTF-8'?>
<!-- PlotJuggler layout of ballscrew_thermal: measured vs predicted sensors, offset,
     linear compensation. File > Load layout, then load a bag (MCAP) made by
     `ballscrew-thermal record`, `bringup` (with record) or `replay`. -->
<root>
 <tabbed_widget parent="main_window" name="Main Window">
  <Tab containers="1" tab_name="thermal twin">
   <Container>
    <DockSplitter count="3" orientation="-" sizes="0.4;0.3;0.3">
     <DockArea name="sensors: measured vs predicted [degC]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range top="1" bottom="0" left="0" right="1"/>
       <limitY/>
       <curve name="/axis/temperature/front_bearing/temperature" color="#1f77b4"/>
       <curve name="/axis/thermal/predicted/front_bearing/temperature" color="#aec7e8"/>
       <curve name="/axis/temperature/rear_bearing/temperature" color="#2ca02c"/>
       <curve name="/axis/thermal/predicted/rear_bearing/temperature" color="#98df8a"/>
       <curve name="/axis/temperature/nut/temperature" color="#d62728"/>
       <curve name="/axis/thermal/predicted/nut/temperature" color="#ff9896"/>
       <curve name="/axis/temperature/ambient_1/temperature" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="offset [m]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range top="1" bottom="0" left="0" right="1"/>
       <limitY/>
       <curve name="/axis/thermal/offset/data" color="#9467bd"/>
       <curve name="/axis/thermal/linear_compensation/data[0]" color="#8c564b"/>
      </plot>
     </DockArea>
     <DockArea name="axis position [m]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range top="1" bottom="0" left="0" right="1"/>
       <limitY/>
       <curve name="/axis/joint_states/x/position" color="#17becf"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <previouslyLoaded_Datafiles/>
</root>
