<?xml version="1.0" encoding="UTF-8"?>
<TimeSeries xmlns="http://www.wldelft.nl/fews/PI" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation="http://www.wldelft.nl/fews/PI http://fews.wldelft.nl/schemas/version1.0/pi-schemas/pi_timeseries.xsd" version="1.2">
    <timeZone>1.0</timeZone>

    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_1</locationId>
            <parameterId>Q.fcst</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_1</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="200.0" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="223.971" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="242.074" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="249.875" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="245.465" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="229.924" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="207.056" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="182.461" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_1</locationId>
            <parameterId>Q.fcst.std</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_1</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="20" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="20" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="20" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="20" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="20" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="20" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="20" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="20" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_2</locationId>
            <parameterId>Q.fcst</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_2</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="300.0" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="323.971" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="342.074" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="349.875" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="345.465" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="329.924" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="307.056" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="282.461" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_2</locationId>
            <parameterId>Q.fcst.std</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_2</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="30" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="30" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="30" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="30" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="30" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="30" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="30" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="30" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_3</locationId>
            <parameterId>Q.fcst</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_3</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="400.0" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="423.971" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="442.074" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="-999.0" flag="9"/>
        <event date="2005-10-19" time="02:15:00" value="445.465" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="429.924" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="407.056" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="382.461" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_3</locationId>
            <parameterId>Q.fcst.std</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_3</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="40" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="40" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="40" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="40" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="40" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="40" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="40" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="40" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_4</locationId>
            <parameterId>Q.fcst</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_4</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="500.0" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="523.971" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="542.074" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="549.875" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="545.465" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="529.924" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="507.056" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="482.461" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_4</locationId>
            <parameterId>Q.fcst.std</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_4</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="50" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="50" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="50" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="50" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="50" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="50" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="50" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="50" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_5</locationId>
            <parameterId>Q.fcst</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_5</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="600.0" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="623.971" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="642.074" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="649.875" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="645.465" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="629.924" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="607.056" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="582.461" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_5</locationId>
            <parameterId>Q.fcst.std</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_5</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="60" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="60" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="60" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="60" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="60" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="60" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="60" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="60" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_6</locationId>
            <parameterId>Q.fcst</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_6</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="700.0" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="723.971" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="742.074" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="749.875" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="745.465" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="729.924" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="707.056" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="682.461" flag="0"/>
    </series>
    <series>
        <header>
            <type>mean</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_LOC_6</locationId>
            <parameterId>Q.fcst.std</parameterId>
            <timeStep unit="second" multiplier="900"/>
            <startDate date="2005-10-19" time="01:15:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="01:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_LOC_6</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="01:15:00" value="70" flag="0"/>
        <event date="2005-10-19" time="01:30:00" value="70" flag="0"/>
        <event date="2005-10-19" time="01:45:00" value="70" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="70" flag="0"/>
        <event date="2005-10-19" time="02:15:00" value="70" flag="0"/>
        <event date="2005-10-19" time="02:30:00" value="70" flag="0"/>
        <event date="2005-10-19" time="02:45:00" value="70" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="70" flag="0"/>
    </series>
</TimeSeries>
