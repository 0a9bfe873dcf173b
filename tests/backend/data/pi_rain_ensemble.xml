<?xml version="1.0" encoding="UTF-8"?>
<TimeSeries xmlns="http://www.wldelft.nl/fews/PI" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation="http://www.wldelft.nl/fews/PI http://fews.wldelft.nl/schemas/version1.0/pi-schemas/pi_timeseries.xsd" version="1.2">
    <timeZone>0.0</timeZone>

    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_1</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>0</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_1</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="1.0" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="2.0" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="3.0" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_2</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>0</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_2</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="1.25" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="2.25" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="3.25" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_3</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>0</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_3</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="1.5" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="2.5" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="3.5" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_4</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>0</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_4</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="1.75" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="2.75" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="3.75" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_1</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>1</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_1</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="1.5" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="2.5" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="3.5" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_2</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>1</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_2</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="1.75" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="2.75" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="3.75" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_3</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>1</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_3</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="2.0" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="3.0" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="4.0" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_4</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>1</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_4</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="2.25" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="3.25" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="4.25" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_1</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>2</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_1</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="2.0" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="3.0" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="4.0" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_2</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>2</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_2</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="2.25" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="3.25" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="4.25" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_3</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>2</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_3</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="2.5" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="3.5" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="4.5" flag="0"/>
    </series>
    <series>
        <header>
            <type>accumulative</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>RAIN_4</locationId>
            <parameterId>P.fcst</parameterId>
            <ensembleId>ECMWF-EPS</ensembleId>
            <ensembleMemberIndex>2</ensembleMemberIndex>
            <timeStep unit="hour" multiplier="1"/>
            <startDate date="2005-10-19" time="01:00:00"/>
            <endDate date="2005-10-19" time="03:00:00"/>
            <forecastDate date="2005-10-19" time="00:00:00"/>
            <missVal>-999.0</missVal>
            <stationName>RAIN_4</stationName>
            <units>mm</units>
        </header>
        <event date="2005-10-19" time="01:00:00" value="2.75" flag="0"/>
        <event date="2005-10-19" time="02:00:00" value="3.75" flag="0"/>
        <event date="2005-10-19" time="03:00:00" value="4.75" flag="0"/>
    </series>
</TimeSeries>
