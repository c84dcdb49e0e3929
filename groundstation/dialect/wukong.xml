<?xml version="1.0"?>
<!-- The Wukong-Omni firmware's MAVLink dialect: the single source of truth for what the
     firmware adds to MAVLink. The ground station, the emulated firmware and the missions all
     import the module mavgen makes from this file (groundstation/dialect/wukong.py).
     Regenerate with: python -m groundstation.dialect._generate -->
<mavlink>
  <include>development.xml</include>
  <version>1</version>
  <dialect>0</dialect>
  <enums>
    <enum name="WUKONG_CMD">
      <description>Commands of the Wukong firmware. They travel in the MAV_CMD field of
        COMMAND_LONG, COMMAND_INT and MISSION_ITEM_INT. WUKONG_CMD_SET_DOMAIN uses the id
        common.xml reserves as MAV_CMD_USER_1, so tools without this dialect show it by that
        name (mavgen refuses a second name for one MAV_CMD value).</description>
      <entry value="31010" name="WUKONG_CMD_SET_DOMAIN" hasLocation="false" isDestination="false">
        <description>Switch the vehicle to another domain: run the transition sequence (arms,
          tilt, motor direction) to the target domain where the vehicle is. As a command the
          vehicle answers MAV_RESULT_IN_PROGRESS with progress in percent while the
          transition runs, then ACCEPTED; it refuses with DENIED and a STATUSTEXT giving the
          interlock that failed. As a mission item the navigator waits for the transition to
          finish before it goes on.</description>
        <param index="1" label="Domain" enum="WUKONG_DOMAIN">Target domain.</param>
        <param index="2" label="Force">21196 skips the interlocks (operator override), 0 otherwise.</param>
        <param index="3">Reserved (0)</param>
        <param index="4">Reserved (0)</param>
        <param index="5">Reserved (0)</param>
        <param index="6">Reserved (0)</param>
        <param index="7">Reserved (0)</param>
      </entry>
    </enum>
    <enum name="WUKONG_DOMAIN">
      <description>The domain the vehicle moves in. Its value is param1 of
        WUKONG_CMD_SET_DOMAIN and the low 8 bits of HEARTBEAT.custom_mode.</description>
      <entry value="0" name="WUKONG_DOMAIN_AIR">
        <description>Flying: arms out, propellers up.</description>
      </entry>
      <entry value="1" name="WUKONG_DOMAIN_LAND">
        <description>Driving on land on the four wheels.</description>
      </entry>
      <entry value="2" name="WUKONG_DOMAIN_UNDERWATER">
        <description>Diving: depth hold and swimming under water.</description>
      </entry>
      <entry value="3" name="WUKONG_DOMAIN_SURFACE">
        <description>Driving on the water surface.</description>
      </entry>
    </enum>
    <enum name="WUKONG_CUSTOM_MODE_FLAG" bitmask="true">
      <description>HEARTBEAT.custom_mode is PX4's layout (main mode in bits 16-23, AUTO sub
        mode in bits 24-31) with the low 16 bits, reserved in PX4, used by Wukong: bits 0-7
        hold the WUKONG_DOMAIN and these flags follow.</description>
      <entry value="256" name="WUKONG_CUSTOM_MODE_FLAG_TRANSITION">
        <description>A domain transition is running.</description>
      </entry>
    </enum>
    <enum name="WUKONG_PX4_MAIN_MODE">
      <description>PX4's main modes (px4_custom_mode.h), bits 16-23 of custom_mode.</description>
      <entry value="1" name="WUKONG_PX4_MAIN_MODE_MANUAL"/>
      <entry value="2" name="WUKONG_PX4_MAIN_MODE_ALTCTL"/>
      <entry value="3" name="WUKONG_PX4_MAIN_MODE_POSCTL"/>
      <entry value="4" name="WUKONG_PX4_MAIN_MODE_AUTO"/>
      <entry value="5" name="WUKONG_PX4_MAIN_MODE_ACRO"/>
      <entry value="6" name="WUKONG_PX4_MAIN_MODE_OFFBOARD"/>
      <entry value="7" name="WUKONG_PX4_MAIN_MODE_STABILIZED"/>
    </enum>
    <enum name="WUKONG_PX4_AUTO_MODE">
      <description>PX4's AUTO sub modes (px4_custom_mode.h), bits 24-31 of custom_mode.</description>
      <entry value="1" name="WUKONG_PX4_AUTO_MODE_READY"/>
      <entry value="2" name="WUKONG_PX4_AUTO_MODE_TAKEOFF"/>
      <entry value="3" name="WUKONG_PX4_AUTO_MODE_LOITER"/>
      <entry value="4" name="WUKONG_PX4_AUTO_MODE_MISSION"/>
      <entry value="5" name="WUKONG_PX4_AUTO_MODE_RTL"/>
      <entry value="6" name="WUKONG_PX4_AUTO_MODE_LAND"/>
    </enum>
  </enums>
  <messages/>
</mavlink>
