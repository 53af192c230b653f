<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!-- human drivers: Krauss car following, SL2015 sublane lane changing (defaults, except:
         impatience and assertiveness, so that a car waiting to merge accepts smaller gaps, and
         lateral speed/acceleration 2 m/s, 2 m/s^2 (SUMO's defaults are 1 and 1), so that a car
         does not straddle two lanes for long; with the defaults, straddling cars that reach
         the end of the ending lane deadlock with the follower in the target lane);
         speeds spread +-10 % around the 80 km/h limit; dimensions typical of the dataset. -->
    <vType id="human" vClass="passenger" length="4.6" width="1.8" minGap="2.0"
           accel="2.6" decel="4.5" emergencyDecel="9.0" sigma="0.5" tau="1.0"
           speedFactor="normc(1.0,0.1,0.6,1.4)"
           carFollowModel="Krauss" laneChangeModel="SL2015"
           lcImpatience="1.0" lcTimeToImpatience="5" lcAssertive="1.5"
           lcAccelLat="2.0" maxSpeedLat="2.0"/>
    <!-- externally controlled cars (bridge.sim) -->
    <vType id="controlled" vClass="passenger" length="4.6" width="1.8" minGap="0.5"
           accel="4.0" decel="6.0" emergencyDecel="9.0" sigma="0.0" tau="1.0"
           speedFactor="1.0" carFollowModel="Krauss" laneChangeModel="SL2015"
           lcAccelLat="50" maxSpeedLat="5" latAlignment="center" color="1,0,0"/>
</additional>
